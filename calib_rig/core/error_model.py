"""The accelerometer error model of eq. 2.3 / 2.55–2.57 and its inverse.

With the 3x3 scale-and-misalignment matrix

        | SFx  θxy  θxz |
    M = | θyx  SFy  θyz |
        | θzx  θzy  SFz |

the sensor output is z = M a − β + v (eq. 2.57 written as a matrix), so the
correction a user applies to a raw reading is a = M⁻¹ (z + β).
"""

from __future__ import annotations

from typing import cast

import numpy as np
import numpy.typing as npt

from calib_rig.core.parameters import BIAS_SLICE, N_PARAMETERS


def scale_misalignment_matrix(state: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """M of the module docstring from a 12-vector in eq. 2.55 order."""
    th_xy, th_xz, th_yx, th_yz, th_zx, th_zy, sf_x, sf_y, sf_z = state[:9]
    return np.array([
        [sf_x, th_xy, th_xz],
        [th_yx, sf_y, th_yz],
        [th_zx, th_zy, sf_z],
    ])


def apply_errors(state: npt.NDArray[np.float64], accel_true_mps2: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Sensor output without noise, z = M a − β, for one (3,) or many (N, 3) inputs."""
    accel = np.asarray(accel_true_mps2, dtype=np.float64)
    return accel @ scale_misalignment_matrix(state).T - state[BIAS_SLICE]


def correct_reading(state: npt.NDArray[np.float64], accel_measured_mps2: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """The user's correction a = M⁻¹ (z + β), for (3,) or (N, 3) readings."""
    measured = np.asarray(accel_measured_mps2, dtype=np.float64)
    # numpy's stubs type linalg results as floating[Any]; float64 in, float64 out.
    solved = np.linalg.solve(scale_misalignment_matrix(state), (measured + state[BIAS_SLICE]).T)
    return cast('npt.NDArray[np.float64]', solved.T)


def measurement_matrix(accel_ref_mps2: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """The 3x12 H row block of eq. 2.57 for one reference input a = (ax, ay, az).

    Row i holds a_j, a_k in its two misalignment columns, a_i in its scale
    column and −1 in its bias column, so that H @ x = M a − β.
    """
    block: npt.NDArray[np.float64] = measurement_matrices(np.asarray(accel_ref_mps2, dtype=float)[np.newaxis, :])[0]
    return block


def measurement_matrices(accel_ref_mps2: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """H blocks for N inputs at once: shape (N, 3, 12), same layout as measurement_matrix."""
    accel = np.atleast_2d(np.asarray(accel_ref_mps2, dtype=float))
    n = accel.shape[0]
    h = np.zeros((n, 3, N_PARAMETERS))
    a_x, a_y, a_z = accel[:, 0], accel[:, 1], accel[:, 2]
    h[:, 0, 0], h[:, 0, 1], h[:, 0, 6], h[:, 0, 9] = a_y, a_z, a_x, -1.0
    h[:, 1, 2], h[:, 1, 3], h[:, 1, 7], h[:, 1, 10] = a_x, a_z, a_y, -1.0
    h[:, 2, 4], h[:, 2, 5], h[:, 2, 8], h[:, 2, 11] = a_x, a_y, a_z, -1.0
    return h
