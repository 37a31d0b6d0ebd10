"""The reference input at an IMU sample time, from the encoder's angle stream.

ω and α at time t come from a least-squares quadratic fit of the unwrapped
table angle over the encoder samples in [t − w, t + w]:

    θ(t_k) ≈ c0 + c1 (t_k − t) + c2 (t_k − t)²,   ω(t) = c1,   α(t) = 2 c2

For the ramp-and-hold profiles of the cell the motion is piecewise
quadratic, so the fit is unbiased except within w of a ramp's corner; it
averages the 19-bit quantisation (2π/P rad) over every sample in the window
instead of differencing two counts twice, which is what eq. 3.1 applied
twice (ω from counts, α from successive ω) would do: at T_s = 2 ms that
differencing gives α noise near 0.3 rad/s², larger than the ramps themselves.
The reference is ready only when encoder samples reach t + w, so w is also
the latency floor of the reference stream.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calib_rig.core.kinematics import (sensor_frame_input_mps2, specific_force_table_frame_mps2,
                                      wrapped_count_difference)


@dataclass(frozen=True, kw_only=True)
class TableMotion:
    """Fitted table motion at one instant."""

    stamp_s: float
    angle_rad: float
    omega_rad_s: float
    alpha_rad_s2: float


class NotReady(Exception):
    """No reference yet for this stamp: the window's far edge has not arrived."""


class NoCoverage(Exception):
    """The encoder stream has a gap at this stamp, or the stamp is older than the history kept."""


class EncoderHistory:
    """Recent (stamp, unwrapped angle) samples and the windowed quadratic fit of the module doc.

    Samples live in numpy arrays (oldest half dropped when full), so finding a
    window is a binary search and the fit is a 3×3 solve of its normal equations.
    """

    def __init__(self, *, half_window_s: float, sample_period_s: float, history_s: float = 5.0):
        if half_window_s <= 0 or sample_period_s <= 0 or half_window_s < sample_period_s:
            raise ValueError('half window and sample period must be > 0, window at least one period')
        self.half_window_s = half_window_s
        self.sample_period_s = sample_period_s
        # A window is complete when it holds at least 80 % of the samples it should: a
        # lost frame or two does not discard an IMU sample, a real gap does.
        self._min_samples = max(3, int(0.8 * (2.0 * half_window_s / sample_period_s + 1)))
        self._capacity = max(int(history_s / sample_period_s) + 1, 4 * self._min_samples)
        self._stamps_s = np.empty(self._capacity)
        self._angles_rad = np.empty(self._capacity)
        self._n = 0

    def append(self, stamp_s: float, angle_unwrapped_rad: float) -> None:
        """Add one encoder sample; stamps must increase (older or repeated ones are ignored)."""
        n = self._n
        if n and stamp_s <= self._stamps_s[n - 1]:
            return
        if n == self._capacity:
            keep = self._capacity // 2
            self._stamps_s[:keep] = self._stamps_s[n - keep:n]
            self._angles_rad[:keep] = self._angles_rad[n - keep:n]
            n = keep
        self._stamps_s[n] = stamp_s
        self._angles_rad[n] = angle_unwrapped_rad
        self._n = n + 1

    @property
    def latest_stamp_s(self) -> float | None:
        return float(self._stamps_s[self._n - 1]) if self._n else None

    def motion_at(self, stamp_s: float) -> TableMotion:
        """The fitted motion at stamp_s, or NotReady / NoCoverage."""
        n = self._n
        stamps = self._stamps_s[:n]
        if not n or stamps[-1] < stamp_s + self.half_window_s:
            raise NotReady(stamp_s)
        lo = int(np.searchsorted(stamps, stamp_s - self.half_window_s, side='left'))
        hi = int(np.searchsorted(stamps, stamp_s + self.half_window_s, side='right'))
        if lo == 0 and stamps[0] > stamp_s - self.half_window_s + self.sample_period_s:
            raise NoCoverage(stamp_s)
        if hi - lo < self._min_samples:
            raise NoCoverage(stamp_s)
        tau_s = stamps[lo:hi] - stamp_s
        # Centre the angle on the first sample: keeps the fit well conditioned after many turns.
        offset = self._angles_rad[lo]
        angle = self._angles_rad[lo:hi] - offset
        # Normal equations of θ ≈ c0 + c1 τ + c2 τ²: (Σ τ^(i+j)) c = Σ τ^i θ.
        t1, t2 = tau_s, tau_s * tau_s
        s1, s2, s3, s4 = t1.sum(), t2.sum(), (t2 * t1).sum(), (t2 * t2).sum()
        normal = np.array([[hi - lo, s1, s2], [s1, s2, s3], [s2, s3, s4]])
        rhs = np.array([angle.sum(), (t1 * angle).sum(), (t2 * angle).sum()])
        c0, c1, c2 = np.linalg.solve(normal, rhs)
        return TableMotion(stamp_s=stamp_s, angle_rad=math.fmod(c0 + offset, 2 * math.pi),
                           omega_rad_s=float(c1), alpha_rad_s2=float(2.0 * c2))


def reference_accel_sensor_mps2(motion: TableMotion, *, transform: np.ndarray, radius_m: float) -> np.ndarray:
    """a = T (α r, ω² r, g): the reference specific force in the sensor frame (kinematics module)."""
    table = specific_force_table_frame_mps2(motion.omega_rad_s, motion.alpha_rad_s2, radius_m=radius_m)
    return sensor_frame_input_mps2(transform, table)


def unwrap_counts(previous_unwrapped: int | None, counts: int, *, counts_per_rev: int) -> int:
    """Continue an unwrapped count across the encoder's wrap at P counts."""
    if previous_unwrapped is None:
        return counts
    return previous_unwrapped + int(wrapped_count_difference(counts, previous_unwrapped,
                                                             counts_per_rev=counts_per_rev))
